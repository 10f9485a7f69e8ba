"""Sweeps and decision rules (clp.sweeps) and the report command (clp.report)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clp.evaluation import Condition, Trace, evaluate, outcomes_from_traces
from clp.model_io import save_model_set
from clp.recognition import hypothesis_labels
from clp.recordings import write_dataset
from clp.report import ABLATIONS, FIGURES, ReportConfig, condition_label, ordinal
from clp.sweeps import (
    Job,
    Recognizers,
    adaptive_decision,
    best_threshold,
    occlusion_detected,
    prefix_accuracy,
    prefix_decision,
    run_jobs,
    success_grid,
)
from server.cli import main
from tests.helpers import assert_close


def _trace(errors, t=None, onset=0.0, end=1.0, label="a") -> Trace:
    errors = np.asarray(errors, dtype=float)
    t = np.linspace(0.0, 1.0, len(errors)) if t is None else np.asarray(t, dtype=float)
    return Trace("r", label, t, errors, onset, end)


def test_occluding_zero_percent_equals_no_occlusion(small_dataset, small_model_set):
    recs = small_dataset.test()[:6]
    jobs = [Job("CLP"), *(Job("CLP", Condition(s, 0.0)) for s in ("begin", "middle", "end"))]
    plain, *occluded = run_jobs(Recognizers(small_model_set), recs, jobs)
    for runs in occluded:
        for a, b in zip(plain, runs, strict=True):
            assert_close(a.errors, b.errors)


def test_speed_one_equals_the_plain_evaluation(small_dataset, small_model_set):
    ms = small_model_set
    recs = small_dataset.test()[::3]
    labels = hypothesis_labels(ms.actions, ms.objects)
    (runs,) = run_jobs(Recognizers(ms), recs, [Job("CLP", Condition(speed=1.0))], workers=2)
    swept = outcomes_from_traces(runs, labels, 4.0)
    plain = evaluate(ms, recs)
    assert swept.to_dict() == plain.to_dict()


def test_jobs_keep_the_order_of_recordings_with_workers(small_dataset, small_model_set):
    recs = small_dataset.test()[:5]
    jobs = [Job("CLP"), Job("CLP", Condition(speed=2.0), recordings=(4, 1))]
    one = run_jobs(Recognizers(small_model_set), recs, jobs, workers=1, chunk=2)
    two = run_jobs(Recognizers(small_model_set), recs, jobs, workers=2, chunk=2)
    assert [t.name for t in one[0]] == [r.name for r in recs]
    assert [t.name for t in one[1]] == [recs[1].name, recs[4].name]
    for a, b in zip(one[0] + one[1], two[0] + two[1], strict=True):
        assert_close(a.errors, b.errors)


def test_occlusion_is_detected_after_the_gap_and_stays():
    t = np.arange(10) * 0.05
    seen = np.array([1, 1, 0, 0, 0, 1, 1, 1, 1, 1], dtype=bool)
    # Last seen at 0.05; 0.20 is the first sample more than 0.12 s later.
    assert occlusion_detected(t, seen, 0.12).tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1, 1]
    # A leading gap counts from the first time stamp; the sample that ends it reveals it.
    lead = np.array([0, 0, 0, 1, 1, 1, 1, 1, 1, 1], dtype=bool)
    assert occlusion_detected(t, lead, 0.12).tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1, 1]
    assert not occlusion_detected(t, np.ones(10, bool), 0.06).any()


def test_adaptive_threshold_decides_on_frozen_errors_after_the_gap():
    margin = np.log(3.0)  # between Υ = 2 and Υ = 4
    errors = np.array([[0, 0], [0, 0.5 * margin], [0, margin], [0, margin], [0, margin]])
    tr = _trace(errors, t=[0.0, 0.1, 0.2, 0.3, 0.4])
    seen = np.array([1, 1, 1, 0, 0], dtype=bool)
    assert tr.decision(4.0) == (None, None)
    assert adaptive_decision(tr, seen, 4.0, 2.0, 0.15) == (0, 0.4)
    # Same threshold or nothing missing: the plain rule.
    assert adaptive_decision(tr, seen, 4.0, 4.0, 0.15) == tr.decision(4.0)
    assert adaptive_decision(tr, np.ones(5, bool), 4.0, 2.0, 0.15) == tr.decision(4.0)


def test_prefix_decision_reads_the_best_hypothesis_at_the_fraction():
    errors = np.array([[0, 0], [2, 1], [1, 2], [0, 3]], dtype=float)
    tr = _trace(errors, t=[0.0, 1.0, 2.0, 3.0], onset=1.0, end=3.0, label="b")
    assert prefix_decision(tr, 0.0) == 1  # t = 1
    assert prefix_decision(tr, 0.49) == 1
    assert prefix_decision(tr, 0.5) == 0  # t = 2
    not_started = _trace(np.zeros((4, 2)), t=[0, 1, 2, 3], onset=1.0, end=3.0)
    assert prefix_decision(not_started, 1.0) is None
    assert_close(prefix_accuracy([tr], ["a", "b"], [0.0, 0.5, 1.0]), [1.0, 0.0, 0.0])


def test_success_grid_and_best_threshold():
    t = np.arange(4.0)
    # (The movement ends with the trace: no decision is late.)
    good = _trace([[0, 0], [0, 1], [0, 2], [0, 3]], t=t, end=3.0, label="a")  # margin grows to 3
    bad = _trace([[0, 0], [1, 0], [0, 2.5], [0, 2.5]], t=t, end=3.0, label="a")  # wrong first
    labels = ["a", "b"]
    grid = (1.5, np.exp(1.5), np.exp(2.8))
    succ = success_grid([good, bad], labels, grid)
    for u, s in zip(grid, succ, strict=True):
        assert s == outcomes_from_traces([good, bad], labels, u).success_rate
    assert_close(succ, [0.5, 1.0, 0.5])
    assert best_threshold(grid, succ) == (grid[1], 1.0)
    assert best_threshold((1.0, 2.0, 3.0), np.array([0.5, 0.9, 0.9])) == (2.0, 0.9)


def test_report_config_refuses_grids_without_the_plain_condition():
    with pytest.raises(ValueError, match="occluded_fractions"):
        ReportConfig(occluded_fractions=(0.1, 0.2))


def test_report_runs_on_the_small_set_and_writes_every_figure(
    tmp_path, small_dataset, small_model_set
):
    models, data, out = tmp_path / "models", tmp_path / "data", tmp_path / "report"
    save_model_set(small_model_set, models)
    write_dataset(data, small_dataset)
    code = main(["report", str(models), str(data), "--out", str(out), "--quick", "--workers", "1"])
    assert code == 0
    for name in FIGURES:
        assert (out / name).stat().st_size > 1000, name
    text = (out / "REPORT.md").read_text()
    for name in FIGURES:
        assert f"({name})" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["methods"] == ["CLP", "CLP-paper", "DMP", "DTW"]
    assert rep["n_test"] == len(small_dataset.test()[::4])
    # 0 % occluded and speed 1 are the plain traces.
    plain = rep["clp"]["success_rate"]
    for scen in ("begin", "middle", "end"):
        assert rep["occlusion"][scen]["CLP_all"][0]["success_rate"] == plain
    speeds = rep["speed"]["speeds"]
    assert rep["speed"]["thresholds"]["4.0"][speeds.index(1.0)] == plain
    # The ablations: the default row is the plain CLP, the paper's row is CLP-paper.
    abl = rep["ablations"]
    assert abl["conditions"] == ["plain", "speed 2×"]
    rows = {row["name"]: row["results"] for row in abl["rows"]}
    assert len(rows) == len(ABLATIONS)
    assert rows[ABLATIONS[0][0]][0] == {k: rep["clp"][k] for k in rows[ABLATIONS[0][0]][0]}
    assert rows[ABLATIONS[-1][0]][0] == rep["side_by_side"]["CLP-paper"]["plain"]
    assert "## Ablations" in text


def test_ordinal_suffixes():
    assert [ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22, 102, 111)] == [
        "1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "102nd", "111th",
    ]  # fmt: skip


def test_condition_labels():
    assert condition_label(Condition()) == "plain"
    assert condition_label(Condition(speed=0.5)) == "speed 0.5×"
    assert condition_label(Condition("begin", 0.4)) == "40 % occluded, beginning"
